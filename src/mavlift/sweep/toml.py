"""A run's configs: the sweep's base config (and the emulator's file) with the run's axis values set, as parsed
TOML documents, and a small writer for them (the standard library reads TOML but does not write it).

Where each axis goes is ``mavlift.sweep.spec``'s module docstring.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from mavlift.config.files import read_toml
from mavlift.sweep.targets import BOTH_WAY_FAULTS, EMULATOR_TARGETS, PLANT3D_TARGETS

if TYPE_CHECKING:
    from mavlift.sweep.spec import SweepSpec

#: The emulator's fast [fidelity] switches (sim_plant.config.FAST_FIDELITY_TOML; mavlift does not import the
#: emulator, so they are repeated here: docs/emulator.md "Fidelity").
FAST_FIDELITY: dict[str, Any] = {
    "heartbeat_on_change": True,
    "land_detector": "contact",
    "land_crawl": False,
    "failsafe_descent": False,
    "ekf_z_offset_m": 0.0,
}


@dataclass(frozen=True)
class RunConfigs:
    """What one run flies: the scenario / mission document, the emulator's document (emulator targets, else
    None) and the law (``mission.law``, the base's if no axis sets it)."""

    scenario: dict[str, Any]
    emulator: dict[str, Any] | None
    law: str

    def scenario_toml(self) -> str:
        return dump_toml(self.scenario)

    def emulator_toml(self) -> str | None:
        return None if self.emulator is None else dump_toml(self.emulator)


def _set(doc: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    node = doc
    for k in keys[:-1]:
        nxt = node.get(k)
        if not isinstance(nxt, dict):
            nxt = {}
            node[k] = nxt
        node = nxt
    node[keys[-1]] = copy.deepcopy(value)


def materialise(spec: SweepSpec, values: Mapping[str, Any]) -> RunConfigs:
    """The base config (and emulator file) with ``values`` set (axis name -> value; ``repeat`` is only a count)."""

    scen = copy.deepcopy(dict(spec.base_doc))
    emu: dict[str, Any] | None = None
    if spec.target in EMULATOR_TARGETS:
        emu = read_toml(spec.emulator) if spec.emulator is not None else {}
        if spec.fast_emulator:
            emu.setdefault("fidelity", {}).update(FAST_FIDELITY)
    for name, v in values.items():
        head, _, rest = name.partition(".")
        if name == "repeat":
            continue
        if name == "law":
            _set(scen, "mission.law", v)
        elif name == "seed":
            if spec.target in PLANT3D_TARGETS:
                _set(scen, "plant.seed", v)
            if emu is not None:
                _set(emu, "faults.seed", v)
                _set(emu, "swing_sensor.seed", v)
        elif name == "wind":
            if spec.target in PLANT3D_TARGETS:
                _set(scen, "plant.wind_enu_m_s", v)
            elif emu is not None:
                _set(emu, "plant.wind_force_n", v)
            else:
                raise ValueError(f"wind: no wind on target {spec.target!r} (the 3-D plant or the emulator)")
        elif head == "faults":
            assert emu is not None
            if rest in BOTH_WAY_FAULTS:
                base, _, unit = rest.partition("_")
                for d in ("down", "up"):
                    _set(emu, f"faults.{base}_{d}{'_' + unit if unit else ''}", v)
            else:
                _set(emu, f"faults.{rest}", v)
        elif head == "emulator":
            assert emu is not None
            _set(emu, rest, v)
        else:
            _set(scen, name, v)
    law = (scen.get("mission") or {}).get("law", "energy")
    return RunConfigs(scen, emu, str(law))


# --- writing ------------------------------------------------------------------------------------------------


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _emit(doc: Mapping[str, Any], path: str, out: list[str]) -> None:
    plain = [(k, v) for k, v in doc.items() if not isinstance(v, dict) and not _is_table_array(v)]
    for k, v in plain:
        out.append(f"{_key(k)} = {_value(v)}")
    for k, v in doc.items():
        sub = f"{path}.{_key(k)}" if path else _key(k)
        if isinstance(v, dict):
            out.append(f"\n[{sub}]")
            _emit(v, sub, out)
        elif _is_table_array(v):
            for item in v:
                out.append(f"\n[[{sub}]]")
                _emit(item, sub, out)


def dump_toml(doc: Mapping[str, Any]) -> str:
    """``doc`` (a parsed TOML document: tables, arrays of tables, strings, numbers, booleans, lists) as TOML
    text that ``tomllib`` reads back to an equal document."""
    out: list[str] = []
    _emit(doc, "", out)
    return "\n".join(out).lstrip("\n") + "\n"
