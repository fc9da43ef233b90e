"""One error tree: every exception class mavlift and the emulator define derives from
``mavlift.errors.MavliftError`` and keeps its standard base, so ``except MavliftError`` catches all of them
and every ``except ValueError`` (``TimeoutError``, ``OSError``...) written before still does."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import mavlift
import sim_plant
from mavlift.errors import FieldError, MavliftError, UsageError

ROOT = Path(__file__).resolve().parents[1]


def _exception_classes() -> list[type[BaseException]]:
    """Every exception class defined (not merely imported) in a module of mavlift or sim_plant."""
    found: list[type[BaseException]] = []
    for pkg in (mavlift, sim_plant):
        names = [pkg.__name__] + [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")]
        for name in names:
            if name.rsplit(".", 1)[-1] == "__main__":
                continue  # running it is the program, importing it would run it
            module = importlib.import_module(name)
            for _, obj in inspect.getmembers(module, inspect.isclass):
                if issubclass(obj, BaseException) and obj.__module__ == name:
                    found.append(obj)
    return found


def test_the_walk_finds_the_known_classes() -> None:
    # If the walk found nothing (a broken import path), the next test would pass vacuously.
    names = {c.__name__ for c in _exception_classes()}
    assert {"ConfigError", "LinkError", "WaitTimeoutError", "BindError", "PlantError", "MissionAbortError"} <= names


def test_every_exception_class_derives_from_mavlift_error() -> None:
    outside = [f"{c.__module__}.{c.__qualname__}" for c in _exception_classes() if not issubclass(c, MavliftError)]
    assert outside == []


@pytest.mark.parametrize(
    ("where", "name", "std"),
    [
        ("mavlift.config.files", "ConfigError", ValueError),
        ("mavlift.link.signing", "SigningKeyError", ValueError),
        ("mavlift.link.urls", "LinkUrlError", ValueError),
        ("mavlift.link.px4", "UnsupportedModeError", ValueError),
        ("mavlift.link.transport", "LinkError", ConnectionError),
        ("mavlift.offboard.fleet", "WaitTimeoutError", TimeoutError),
        ("mavlift.offboard.actions", "CommandError", RuntimeError),
        ("mavlift.backends.emulator_process", "EmulatorError", RuntimeError),
        ("sim_plant.plant", "PlantError", RuntimeError),
        ("sim_plant.server", "BindError", OSError),
    ],
)
def test_each_keeps_its_standard_base(where: str, name: str, std: type[BaseException]) -> None:
    cls = getattr(importlib.import_module(where), name)
    assert issubclass(cls, MavliftError) and issubclass(cls, std)


def test_a_field_error_says_owner_key_and_problem() -> None:
    from mavlift.model.params import PlantParams

    with pytest.raises(FieldError) as info:
        PlantParams(m1=1.0, m2=1.0, m3=-5.0, l0=1.0, l1=1.0, l2=1.0, l3=1.0)
    e = info.value
    assert (e.owner, e.key, e.field) == ("params", "m3", "params.m3") and "positive" in e.problem
    assert str(e) == f"params.m3: {e.problem}" and isinstance(e, ValueError)


def test_the_cli_turns_any_mavlift_error_into_one_line_exit_2(tmp_path: Path) -> None:
    # A UsageError (bad --n) and a LinkUrlError (bad --url) take the same path: one line, exit 2.
    assert issubclass(UsageError, MavliftError)
    for args, needle in (
        (["montecarlo", str(ROOT / "configs" / "paper_group1.toml"), "--n", "0"], "--n must be at least 1"),
        (["status", "--url", "udpin://nowhere:99999"], "udpin://nowhere:99999"),
    ):
        r = subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, cwd=tmp_path,
                           timeout=120)  # fmt: skip
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert r.stderr.startswith("mavlift: error: ") and needle in r.stderr, r.stderr
