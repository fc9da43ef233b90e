"""Property test of the ``mavlift`` command line, called in-process (``cli.main(argv)``) in a scratch folder:
random argument lists end in exit code 0, 1 or 2, never in a traceback, and a usage error (2) is one line.

Nothing flies: ``mission run`` only ever gets configs that fail to load (it loads its config before it opens
a link or starts an emulator), the per-vehicle commands (arm, kill...) only ever get URLs on free loopback
ports nobody sends to, with a short heartbeat timeout, and ``emulate`` (which replaces the process by the
emulator) is never generated.
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from mavlift.backends.emulator_process import free_udp_port
from mavlift.cli import main

ROOT = Path(__file__).resolve().parents[1]
G1 = ROOT / "configs" / "paper_group1.toml"
SITL = ROOT / "configs" / "px4_sitl.toml"
SETTINGS = settings(max_examples=max(200, settings().max_examples), deadline=None)


@dataclass(frozen=True)
class Files:
    root: Path
    good: tuple[str, ...]  # scenario configs that load (a short simulation)
    bad: tuple[str, ...]  # paths that are no loadable config at all
    fly_config: str  # a mission config whose vehicles are on free loopback ports


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Files:
    root = tmp_path_factory.mktemp("cli")
    text = G1.read_text()
    (root / "short.toml").write_text(text.replace("duration_s = 100.0", "duration_s = 0.2"))
    (root / "bad_value.toml").write_text(text.replace("m3 = 5.0 ", "m3 = -5.0 "))
    (root / "nan.toml").write_text(text.replace("m3 = 5.0 ", "m3 = nan "))
    (root / "typo.toml").write_text(text + "\n[sim2]\nx = 1\n")
    (root / "not_toml.toml").write_text("[params\nm1 = ")
    (root / "binary.toml").write_bytes(b"\xff\xfe\x00\x01")
    (root / "emptydir").mkdir()
    (root / "bad_url.toml").write_text(SITL.read_text().replace("udpin://0.0.0.0:14540", "udpin://0.0.0.0:99999"))
    p1, p2 = free_udp_port(), free_udp_port()
    fly = SITL.read_text().replace("udpin://0.0.0.0:14540", f"udpin://127.0.0.1:{p1}")
    (root / "local.toml").write_text(fly.replace("udpin://0.0.0.0:14541", f"udpin://127.0.0.1:{p2}"))
    bad = ("missing.toml", "bad_value.toml", "nan.toml", "typo.toml", "not_toml.toml", "binary.toml", "emptydir",
           "bad_url.toml", "")  # fmt: skip
    return Files(
        root, (str(root / "short.toml"),), tuple(str(root / b) if b else b for b in bad), str(root / "local.toml")
    )


@pytest.fixture(scope="module")
def in_scratch(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    old = Path.cwd()
    tmp_path = tmp_path_factory.mktemp("cwd")
    os.chdir(tmp_path)
    try:
        yield tmp_path
    finally:
        os.chdir(old)


junk = st.sampled_from(["--bogus", "-x", "", "-", "--", "☃", "--law", "--law=mpc", "--n", "--n=-3", "--out",
                        "--url", "--sysid", "--sysid=0", "--vehicle", "--vehicle=3", "--timeout=nan", "-h",
                        "--version", "--all", "--yes", "--watch", "--dry-run", "--emulator", "simulate", "gains",
                        "run", "1e400", "\x00", "--method=euler"])  # fmt: skip
bad_urls = st.sampled_from(["udpin://0.0.0.0:99999", "14540", "ftp://x:1", "udpout://:1", "tcp://bad host!:1",
                            "serial:///dev/nonexistent-fuzz:57600", "udpin://127.0.0.1:²"])  # fmt: skip
timeouts = st.sampled_from(["0.05", "-1", "0", "nan", "inf", "x", "1e-9"])


@st.composite
def argvs(draw: st.DrawFn, files: Files) -> list[str]:
    good_or_bad = st.one_of(st.sampled_from(files.good), st.sampled_from(files.bad))
    bad = st.sampled_from(files.bad)
    cmd = draw(st.sampled_from(["simulate", "montecarlo", "gains", "plot", "mission", "status", "arm", "disarm",
                                "kill", "takeoff", "land", "hold", "", "frobnicate"]))  # fmt: skip
    args: list[str] = [cmd] if cmd else []
    opts: list[list[str]] = []
    if cmd == "simulate":
        args.append(draw(good_or_bad))
        opts = [["--law", draw(st.sampled_from(["energy", "pd", "lqr", "all", "mpc", ""]))],
                ["--method", draw(st.sampled_from(["rk4", "RK45", "euler"]))], ["--out", draw(st.sampled_from(
                    ["o", "", "/proc/nope/x"]))]]  # fmt: skip
        args.append("--no-plots")
    elif cmd == "montecarlo":
        args.append(draw(good_or_bad))
        opts = [["--n", draw(st.sampled_from(["-1", "0", "1", "2", "x", "1e9"]))],
                ["--spread", draw(st.sampled_from(["m3=0.1", "m3=", "zz=0.1", "m3=-2", "m3=nan", ",", "m3=1,m3=2"]))],
                ["--controller", draw(st.sampled_from(["known", "nominal", "x"]))],
                ["--seed", draw(st.sampled_from(["0", "-5", "x"]))], ["--out", draw(st.sampled_from(
                    ["o", "/proc/nope/x"]))]]  # fmt: skip
        args.append("--no-plots")
    elif cmd == "gains":
        args.append(draw(good_or_bad))
    elif cmd == "plot":
        args.append(draw(st.sampled_from([str(files.root / "emptydir"), str(files.root / "short.toml"), "nowhere"])))
    elif cmd == "mission":
        args += ["run", draw(bad)]  # never a config that loads: nothing may fly
        opts = [["--emulator"], ["--dry-run"], ["--url", draw(st.one_of(bad_urls, st.just(files.fly_config)))],
                ["--law", draw(st.sampled_from(["energy", "mpc"]))], ["--out", "o"]]  # fmt: skip
    elif cmd:
        opts = [["--vehicle", draw(st.sampled_from(["1", "2", "3", "x"]))], ["--all"], ["--yes"], ["--watch"],
                ["--sysid", draw(st.sampled_from(["1", "2", "0", "x"]))]]  # fmt: skip
        where = draw(st.sampled_from(["url", "config", "bad_config"]))
        if where == "url":
            args += ["--url", draw(st.one_of(bad_urls, st.just(f"udpin://127.0.0.1:{free_udp_port()}")))]
        else:
            args += ["--config", files.fly_config if where == "config" else draw(bad)]
        args += ["--timeout", draw(timeouts)]  # always given: never the default 5 s wait
    chosen = draw(st.lists(st.sampled_from(range(len(opts))), unique=True, max_size=len(opts))) if opts else []
    for k in chosen:
        args += opts[k]
    if cmd == "montecarlo" and "--n" not in args:
        args += ["--n", "1"]  # never the default 1000 runs
    for _ in range(draw(st.integers(0, 2))):
        args.insert(draw(st.integers(1 if cmd else 0, len(args))), draw(junk))
    if "emulate" in args or (args and args[0] == "emulate"):
        args.remove("emulate")
    return args


@SETTINGS
@given(data=st.data())
def test_random_arguments_exit_0_1_or_2_without_a_traceback(
    files: Files, in_scratch: Path, data: st.DataObject
) -> None:
    argv = data.draw(argvs(files), label="argv")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: --help, --version, usage errors
            code = 0 if exc.code is None else exc.code
    text = err.getvalue()
    event(f"{argv[0] if argv else '(none)'} -> exit {code}")
    assert code in (0, 1, 2), (argv, code, text)
    assert "Traceback" not in text, (argv, text)
    if code == 2:
        errors = [ln for ln in text.splitlines() if ln.strip() and ": warning:" not in ln and ": note:" not in ln]
        assert len(errors) == 1 and "error" in errors[0], (argv, text)


def test_a_negative_seed_is_a_one_line_usage_error_before_any_run(files: Files, in_scratch: Path) -> None:
    # Regression (found by the test above): numpy's bare "expected non-negative integer" came after the
    # first law's progress line, without saying which argument was wrong.
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["montecarlo", files.good[0], "--n", "1", "--seed", "-5", "--no-plots"])
    assert code == 2 and err.getvalue().splitlines() == [
        "mavlift: error: --seed must be a non-negative integer, got -5"
    ]


def test_an_unwritable_out_folder_is_a_one_line_error(files: Files, in_scratch: Path) -> None:
    # Regression (found by the property test): FileNotFoundError came out of main() as a traceback.
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["simulate", files.good[0], "--law", "pd", "--no-plots", "--out", "/proc/nope/x"])
    assert code == 2 and err.getvalue().splitlines() == ["mavlift: error: /proc/nope: No such file or directory"]
