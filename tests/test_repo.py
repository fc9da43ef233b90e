"""The repository keeps its promises: CI runs the README's test command, and the scripts run headless."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", text, flags=re.S)][:2]


def test_readme_opens_with_main_job_and_test_command() -> None:
    main_job, tests = readme_commands()
    assert "pip install" in main_job and "mavlift " in main_job
    assert "pip install" in tests and "pytest" in tests


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    ci = (ROOT / ".ci" / "run").read_text()
    assert readme_commands()[1] in ci.splitlines()


@pytest.mark.slow
def test_bench_sim_runs_headless_small() -> None:
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_sim.py"), "--n", "8", "--loop-n", "2",
                        "--repeat", "1"], capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (
        "speed-up vs the numpy solve_ivp baseline" in r.stdout and "batch vs single runs max |diff| 0.0e+00" in r.stdout
    )
    # The figures come with the conditions they were measured under (issue 13).
    assert "conditions before:" in r.stdout and "conditions after:" in r.stdout and "load average" in r.stdout


def test_readme_layout_names_every_module_package_script_and_doc() -> None:
    text = (ROOT / "README.md").read_text()
    layout = re.search(r"## Layout\n\n```\n(.*?)```", text, flags=re.S)
    assert layout, "README has a Layout block"
    named = set(re.findall(r"[\w.]+/?", layout.group(1)))
    pkg = ROOT / "src" / "mavlift"
    want = [p.name for p in pkg.glob("*.py") if p.name not in ("__init__.py", "__main__.py")]
    want += [f"{p.name}/" for p in pkg.iterdir() if p.is_dir() and p.name != "__pycache__"]
    want += [p.name for p in (ROOT / "scripts").iterdir() if p.is_file()]
    want += [p.name for p in (ROOT / "docs").glob("*.md")] + ["results/", "sim_plant/", "configs/", "tests/"]
    missing = sorted(w for w in want if w not in named)
    assert not missing, f"README's Layout omits {missing}"
