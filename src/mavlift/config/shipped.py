"""The scenario and emulator configs that ship with mavlift (the paper's groups 1-3, PX4 SITL, the emulator).

One source: the repository's ``configs/`` folder. The wheel carries it as the package data ``mavlift/configs/``
(pyproject.toml maps the folder there), so an installed mavlift finds its own default scenario; a source
checkout (an editable install among them) reads the repository's folder itself. ``mavlift configs`` lists them,
``mavlift configs copy NAME`` writes one out to edit, and a bare name such as ``paper_group1.toml`` given where a
config file is expected, with no such file in the current folder, means the shipped one (``resolve_config``).
"""

from __future__ import annotations

import difflib
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

from mavlift.errors import MavliftError

_MAVLIFT_DIR = Path(__file__).resolve().parents[1]  # the mavlift package (this is mavlift/config/shipped.py)
_PACKAGE_DIR = _MAVLIFT_DIR / "configs"  # in a wheel: the package data
_SOURCE_DIR = _MAVLIFT_DIR.parents[1] / "configs"  # in a source checkout: the repository's folder (src/mavlift/..)


class ShippedConfigError(MavliftError, ValueError):
    """No shipped config by that name, or a copy that would overwrite a file; one line."""


@dataclass(frozen=True)
class ShippedConfig:
    name: str  # the file's stem, e.g. "paper_group1"
    path: Path
    description: str  # the file's first comment line


def configs_dir() -> Path:
    """The folder that holds the shipped configs: the package data when installed, else the repository's."""
    if any(_PACKAGE_DIR.glob("*.toml")):
        return _PACKAGE_DIR
    return _SOURCE_DIR


def _description(path: Path) -> str:
    """The first sentence of the file's opening comment."""
    words: list[str] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        words += line.lstrip("#").split()
    text = " ".join(words)
    m = re.search(r"\.(\s|$)", text)
    return text[: m.start() + 1] if m else text


def shipped_configs() -> list[ShippedConfig]:
    """Every shipped config, by name."""
    return [ShippedConfig(p.stem, p, _description(p)) for p in sorted(configs_dir().glob("*.toml"))]


def shipped_config(name: str) -> Path:
    """The path of the shipped config ``name`` (``paper_group1`` or ``paper_group1.toml``)."""
    stem = name.removesuffix(".toml")
    by_name = {c.name: c.path for c in shipped_configs()}
    if stem in by_name:
        return by_name[stem]
    close = difflib.get_close_matches(stem, by_name, n=1)
    hint = f"did you mean {close[0]}? " if close else ""
    raise ShippedConfigError(f"no shipped config {name!r} ({hint}shipped: {', '.join(by_name) or 'none'})")


def resolve_config(arg: str) -> str:
    """A config argument as given, or the shipped config when ``arg`` is a bare file name (no folder) that does
    not exist here but names one (``paper_group1.toml`` or ``paper_group1``). A file in the current folder
    always wins; anything else is left for the reader to report (file not found)."""
    p = Path(arg)
    if p.exists() or p.parent != Path("."):
        return arg
    try:
        return str(shipped_config(arg))
    except ShippedConfigError:
        return arg


def copy_config(name: str, dest: str | Path | None = None, *, force: bool = False) -> Path:
    """Write the shipped config ``name`` to ``dest`` (a file, or a folder to put ``NAME.toml`` in: an existing
    one or a name ending in ``/``; default the current folder), creating parent folders; an existing file is
    replaced only with ``force``."""
    src = shipped_config(name)
    target = Path(src.name) if dest is None else Path(dest)
    if target.is_dir() or str(dest).endswith((os.sep, "/")):
        target = target / src.name
    if target.exists() and not force:
        raise ShippedConfigError(f"{target}: already exists (add --force to replace it)")
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, target)
    return target
