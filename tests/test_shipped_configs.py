"""The configs ship with mavlift: ``mavlift configs`` lists and copies them, a bare shipped name resolves, the
wheel carries them (and every package), and the CLI's help says what each argument is (issue 13 items 3, 8)."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from cli_inprocess import mavlift_in_process as cli

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "configs").glob("*.toml"))


def mavlift(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """The real process, where it matters (the emulator's command line, found from any folder); the checks of
    commands that only read and print run ``cli`` in-process."""
    return subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)  # fmt: skip


def test_configs_lists_every_shipped_file_with_its_description(tmp_path: Path) -> None:
    r = cli("configs", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = {ln.split()[0]: ln for ln in r.stdout.splitlines() if ln and not ln.startswith("(")}
    assert set(rows) == {p.stem for p in CONFIGS}
    for p in CONFIGS:
        first_comment = p.read_text().splitlines()[0].lstrip("#").split()
        assert " ".join(first_comment[:4]) in rows[p.stem], "the description is the file's opening comment"
    assert cli("configs", "list", cwd=tmp_path).stdout == r.stdout


def test_configs_copy_writes_the_file_and_never_overwrites_silently(tmp_path: Path) -> None:
    r = cli("configs", "copy", "paper_group1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "paper_group1.toml"
    assert out.read_bytes() == (ROOT / "configs" / "paper_group1.toml").read_bytes()
    out.write_text("# edited\n")
    r = cli("configs", "copy", "paper_group1.toml", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--force" in r.stderr, r.stderr
    assert out.read_text() == "# edited\n", "a refused copy leaves the user's file"
    assert cli("configs", "copy", "paper_group1", "--force", cwd=tmp_path).returncode == 0
    assert out.read_bytes() == (ROOT / "configs" / "paper_group1.toml").read_bytes()
    # Into a new folder (trailing slash) or a named file, creating the folders.
    assert cli("configs", "copy", "px4_sitl", "new/dir/", cwd=tmp_path).returncode == 0
    assert (tmp_path / "new" / "dir" / "px4_sitl.toml").is_file()
    assert cli("configs", "copy", "paper_group3", "a/b.toml", cwd=tmp_path).returncode == 0
    assert tomllib.loads((tmp_path / "a" / "b.toml").read_text())["name"] == "paper_group3"


def test_configs_copy_unknown_name_is_one_line_with_a_suggestion(tmp_path: Path) -> None:
    r = cli("configs", "copy", "paper_grup1", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "did you mean paper_group1?" in r.stderr, r.stderr
    assert not list(tmp_path.iterdir())


def test_a_bare_shipped_name_resolves_but_a_local_file_wins(tmp_path: Path) -> None:
    r = cli("gains", "paper_group2.toml", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("LQR gains for paper_group2"), r.stderr
    local = tmp_path / "paper_group2.toml"
    local.write_text((ROOT / "configs" / "paper_group1.toml").read_text().replace('"paper_group1"', '"mine"'))
    r = cli("gains", "paper_group2.toml", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("LQR gains for mine"), r.stderr
    # A path with a folder is never redirected: a missing file is the reader's one-line error.
    r = cli("gains", "sub/paper_group1.toml", cwd=tmp_path)
    assert r.returncode == 2 and "file not found" in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_the_emulator_finds_its_default_scenario_outside_the_repo(tmp_path: Path) -> None:
    # Without --scenario, from a folder with no configs/: the shipped paper_group1 (a bad --config makes it
    # stop right after reading the scenario, so nothing binds a port).
    bad = tmp_path / "emu.toml"
    bad.write_text("[network]\napi_bind_port = -1\n")
    r = mavlift("emulate", "--config", str(bad), cwd=tmp_path)
    assert r.returncode == 2 and "api_bind_port" in r.stderr, r.stderr
    assert "scenario" not in r.stderr and "paper_group1" not in r.stderr, r.stderr
    assert r.stderr.startswith("mavlift emulate: error:"), "named as the user called it"


def test_every_argument_of_every_command_has_help() -> None:
    # montecarlo's config, --law, --no-plots and the gains/plot positionals had none (issue 13).
    from mavlift.cli import build_parser

    bare = []

    def walk(p: argparse.ArgumentParser, path: str) -> None:
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sub in a.choices.items():
                    walk(sub, f"{path} {name}")
            elif not isinstance(a, argparse._HelpAction | argparse._VersionAction) and not a.help:
                bare.append(f"{path} {a.option_strings[0] if a.option_strings else a.dest}")

    walk(build_parser(), "mavlift")
    # `emulate` hands everything after it to the emulator, whose own --help describes it.
    assert bare == ["mavlift emulate rest"], bare


@pytest.mark.slow
def test_the_wheel_holds_every_package_and_config(tmp_path: Path) -> None:
    # From a copy: setuptools builds in place, and the repository's build/ must not be touched or used.
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "runs",
                                                              "__pycache__", ".*_cache", ".hypothesis"))  # fmt: skip
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(src)],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("mavlift-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    packages = [p.parent.relative_to(ROOT / "src") for p in (ROOT / "src").rglob("__init__.py")]
    packages += [p.parent.relative_to(ROOT) for p in (ROOT / "sim_plant").rglob("__init__.py")]
    missing = [str(p) for p in packages if f"{p.as_posix()}/__init__.py" not in names]
    assert not missing, f"packages missing from the wheel: {missing}"
    for p in CONFIGS:
        assert f"mavlift/configs/{p.name}" in names, f"{p.name} is not shipped"
