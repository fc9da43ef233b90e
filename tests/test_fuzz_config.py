"""Property tests of the config loaders: a scenario, a mission or an emulator config with any one value
replaced (wrong type, NaN, inf, huge, empty, a table where a number goes...), removed or joined by an
unknown key either loads or fails with the project's one-line ``ConfigError`` (``FILE: FIELD: problem``),
never with another exception; and so does any text that is not TOML at all."""

from __future__ import annotations

import json
import math
import tomllib
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlift.config import ConfigError, load_mission, load_scenario
from sim_plant.config import load_emulator_config

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = settings(max_examples=max(200, settings().max_examples), deadline=None)
CONFIGS = {
    "scenario": (ROOT / "configs" / "paper_group1.toml", load_scenario),
    "mission": (ROOT / "configs" / "px4_sitl.toml", load_mission),
    "emulator": (ROOT / "configs" / "emulator.toml", load_emulator_config),
}


def toml_value(v: Any) -> str:
    """``v`` as a TOML value (tables inline), enough for any document tomllib gives back."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string of printable text is a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_document(d: dict[str, Any]) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in d.items())


def _paths(d: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key and list index in a parsed document, tables and arrays included."""
    out: list[tuple[Any, ...]] = []
    items = d.items() if isinstance(d, dict) else enumerate(d) if isinstance(d, list) else []
    for k, v in items:
        out.append((*prefix, k))
        out += _paths(v, (*prefix, k))
    return out


text = st.text(st.characters(min_codepoint=32, max_codepoint=0x2FFF, exclude_categories=("Cs",)), max_size=12)
scalars = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.sampled_from([0, -1, 1, 255, 256, 65536, -(2**63)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324]),
    text,
    st.sampled_from(["", "nan", "udpin://0.0.0.0:14540", "energy", "north", "api"]),
)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=6) | st.dictionaries(text, inner, max_size=3),
                      max_leaves=8)  # fmt: skip


def _edit(doc: dict[str, Any], path: tuple[Any, ...], op: str, value: Any, new_key: str) -> None:
    parent: Any = doc
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    if op == "replace":
        parent[last] = value
    elif op == "delete":
        del parent[last]
    elif isinstance(parent, dict):  # "add": a key nobody reads, next to the chosen one
        parent.setdefault(new_key, value)


def _load_quietly(fn: Callable[[Path], Any], path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # geometry warnings are not errors
        fn(path)


@pytest.mark.parametrize("which", sorted(CONFIGS))
@SETTINGS
@given(data=st.data())
def test_any_one_bad_value_loads_or_is_a_one_line_config_error(
    which: str, data: st.DataObject, tmp_path_factory: pytest.TempPathFactory
) -> None:
    src, loader = CONFIGS[which]
    doc = tomllib.loads(src.read_text())
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        paths = _paths(doc)
        if not paths:
            break
        path = data.draw(st.sampled_from(paths), label="path")
        op = data.draw(st.sampled_from(["replace", "replace", "delete", "add"]), label="op")
        _edit(doc, path, op, data.draw(values, label="value"), data.draw(text, label="key") or "x")
    path = tmp_path_factory.mktemp(which) / f"{which}.toml"
    path.write_text(toml_document(doc), encoding="utf-8")
    try:
        _load_quietly(loader, path)
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith(f"{path}: ") and len(msg) > len(f"{path}: "), msg


@pytest.mark.parametrize("which", sorted(CONFIGS))
@SETTINGS
@given(raw=st.one_of(st.binary(max_size=200), text.map(str.encode)))
def test_any_file_contents_load_or_are_a_one_line_config_error(
    which: str, raw: bytes, tmp_path_factory: pytest.TempPathFactory
) -> None:
    path = tmp_path_factory.mktemp(which) / "raw.toml"
    path.write_bytes(raw)
    try:
        _load_quietly(CONFIGS[which][1], path)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(f"{path}: ")


def test_the_dumper_round_trips_the_shipped_configs() -> None:
    # The property tests above write their documents with toml_document: it must say what tomllib read.
    for src, _ in CONFIGS.values():
        doc = tomllib.loads(src.read_text())
        assert tomllib.loads(toml_document(doc)) == doc
