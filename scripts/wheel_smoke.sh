#!/usr/bin/env bash
# Does the wheel run? Build it, install it in a fresh venv and, from a folder outside the repository (so no
# source tree can stand in for a missing package or config), run what a new user runs first:
#   mavlift --help, python -m sim_plant --help, an offline simulate and an emulator mission.
# The editable install the tests use hides a package or data file the wheel leaves out (issue 12); this does not.
#
#   scripts/wheel_smoke.sh            (PYTHON=python3.12 scripts/wheel_smoke.sh for another interpreter)
#
# Exit 0 when every step passed; otherwise the failing step's exit code, with its name on stderr.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
python="${PYTHON:-python3}"
work="$(mktemp -d "${TMPDIR:-/tmp}/mavlift-wheel-smoke.XXXXXX")"
trap 'rm -rf "$work"' EXIT

step() {
    local name="$1"
    shift
    echo "wheel smoke: $name"
    if ! "$@"; then
        echo "wheel smoke: FAILED: $name" >&2
        exit 1
    fi
}

# From a clean copy of the tree: setuptools builds in place, and a stale build/lib would put a module deleted from
# the source back into the wheel.
mkdir "$work/src"
tar -C "$repo" --exclude=./.git --exclude=./.venv --exclude=./build --exclude='*.egg-info' --exclude=./runs \
    --exclude=__pycache__ --exclude=.pytest_cache --exclude=.hypothesis -cf - . | tar -C "$work/src" -xf -
step "build the wheel" "$python" -m pip wheel --no-deps --quiet --wheel-dir "$work/dist" "$work/src"
wheel=("$work"/dist/mavlift-*.whl)
# Every package of the source tree (a folder with an __init__.py) is in the wheel, and so is every config.
step "the wheel holds every package" "$python" - "$repo" "${wheel[0]}" <<'PY'
import sys, zipfile
from pathlib import Path

repo, wheel = Path(sys.argv[1]), sys.argv[2]
names = set(zipfile.ZipFile(wheel).namelist())
want = [p.parent.relative_to(repo / "src").as_posix() for p in (repo / "src").rglob("__init__.py")]
want += [p.parent.relative_to(repo).as_posix() for p in (repo / "sim_plant").rglob("__init__.py")]
missing = sorted(pkg for pkg in want if f"{pkg}/__init__.py" not in names)
missing += [f"configs/{p.name}" for p in sorted((repo / "configs").glob("*.toml"))
            if f"mavlift/configs/{p.name}" not in names]
if missing:
    sys.exit(f"missing from {Path(wheel).name}: {', '.join(missing)}")
print(f"{len(want)} packages in {Path(wheel).name}")
PY
step "fresh venv" "$python" -m venv "$work/venv"
step "install ${wheel[0]##*/}" "$work/venv/bin/python" -m pip install --quiet "${wheel[0]}"

cd "$work"  # outside the repository: only the installed wheel can answer
bin="$work/venv/bin"
step "mavlift --help" "$bin/mavlift" --help
step "python -m sim_plant --help" "$bin/python" -m sim_plant --help
step "mavlift configs" "$bin/mavlift" configs
step "mavlift configs copy paper_group1" "$bin/mavlift" configs copy paper_group1 "$work/paper_group1.toml"
step "mavlift simulate (offline)" "$bin/mavlift" simulate "$work/paper_group1.toml" --law energy --no-plots \
    --out "$work/sim"
test -s "$work/sim/energy.csv" || { echo "wheel smoke: FAILED: simulate wrote no energy.csv" >&2; exit 1; }
step "mavlift emulate --help" "$bin/mavlift" emulate --help

# The emulator without --scenario (its default, the shipped paper_group1) up to its ready line, then SIGINT:
# exit 0. Its ports are the OS's pick and it sends to two ports free a moment ago, never to PX4 SITL's 14540/1.
emulate_default() {
    local remote
    remote="$("$bin/python" -c 'import socket
s = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(", ".join(str(x.getsockname()[1]) for x in s))')"
    printf '[network]\napi_bind_port = 0\napi_remote_port = [%s]\ngcs_enabled = false\ncontrol_port = 0\n' \
        "$remote" >"$work/emu.toml"
    "$bin/mavlift" emulate --lockstep --config "$work/emu.toml" >"$work/emu.log" 2>&1 &
    local pid=$! i
    for i in $(seq 600); do
        grep -q '^ready: scenario paper_group1' "$work/emu.log" && break
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.1
    done
    kill -INT "$pid" 2>/dev/null || true
    if ! wait "$pid" || ! grep -q '^ready: scenario paper_group1' "$work/emu.log"; then
        cat "$work/emu.log" >&2
        return 1
    fi
}
step "mavlift emulate (default scenario)" emulate_default
# The main job with a bare shipped name (no such file here: the shipped one).
step "mavlift mission run paper_group1.toml --emulator" "$bin/mavlift" mission run paper_group1.toml --emulator \
    --out "$work/mission"
test -s "$work/mission/summary.json" || { echo "wheel smoke: FAILED: the mission wrote no summary.json" >&2; exit 1; }
echo "wheel smoke: all steps passed"
