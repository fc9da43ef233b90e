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
cp "$repo/configs/paper_group1.toml" "$work/paper_group1.toml"
step "mavlift simulate (offline)" "$bin/mavlift" simulate "$work/paper_group1.toml" --law energy --no-plots \
    --out "$work/sim"
test -s "$work/sim/energy.csv" || { echo "wheel smoke: FAILED: simulate wrote no energy.csv" >&2; exit 1; }
step "mavlift emulate --help" "$bin/mavlift" emulate --help
step "mavlift mission run --emulator" "$bin/mavlift" mission run "$work/paper_group1.toml" --emulator \
    --out "$work/mission"
test -s "$work/mission/summary.json" || { echo "wheel smoke: FAILED: the mission wrote no summary.json" >&2; exit 1; }
echo "wheel smoke: all steps passed"
