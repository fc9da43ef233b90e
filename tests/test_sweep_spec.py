"""The sweep file (mavlift.sweep.spec), the run configs it makes (mavlift.sweep.toml) and the results store
(mavlift.sweep.store): in-process, no cluster. Bad sweep files end in one line and exit 2 through the CLI."""

from __future__ import annotations

import json
import sqlite3
import tomllib
from pathlib import Path

import pytest

from mavlift.config.files import ConfigError, read_toml
from mavlift.sweep.spec import load_sweep_spec
from mavlift.sweep.store import ResultStore, RunRow
from mavlift.sweep.toml import dump_toml, materialise

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"


def write_spec(tmp_path: Path, sweep: str, axes: str = "", name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(f"[sweep]\n{sweep}\n[axes]\n{axes}\n")
    return p


OFFLINE = 'base = "paper_group1.toml"\ntarget = "offline"'
EMULATOR = 'base = "paper_group1.toml"\ntarget = "emulator"'


def test_cross_product_with_repeats_and_stable_ids(tmp_path: Path) -> None:
    p = write_spec(tmp_path, OFFLINE + "\nrepeats = 2", 'law = ["energy", "pd"]\n"plant.m3" = [4.0, 5.0, 6.0]')
    runs = load_sweep_spec(p).runs()
    assert len(runs) == 2 * 3 * 2
    assert len({r.run_id for r in runs}) == len(runs)
    assert {(r.values["law"], r.values["plant.m3"], r.repeat) for r in runs} == {
        (law, m3, k) for law in ("energy", "pd") for m3 in (4.0, 5.0, 6.0) for k in (0, 1)
    }
    # The same run has the same id when the file is read again with its axes in another order (resume finds it).
    q = write_spec(
        tmp_path, OFFLINE + "\nrepeats = 2", '"plant.m3" = [6.0, 4.0, 5.0]\nlaw = ["pd", "energy"]', "q.toml"
    )
    again = {(r.values["law"], r.values["plant.m3"], r.repeat): r.run_id for r in load_sweep_spec(q).runs()}
    assert {(r.values["law"], r.values["plant.m3"], r.repeat): r.run_id for r in runs} == again


def test_list_mode_zips_and_random_mode_draws_within_ranges(tmp_path: Path) -> None:
    p = write_spec(tmp_path, OFFLINE + '\nmode = "list"', 'law = ["energy", "pd"]\n"plant.m3" = [4.0, 6.0]')
    assert [(r.values["law"], r.values["plant.m3"]) for r in load_sweep_spec(p).runs()] == [
        ("energy", 4.0),
        ("pd", 6.0),
    ]
    r = write_spec(tmp_path, OFFLINE + '\nmode = "random"\nsamples = 20\nseed = 3',
                   'law = ["energy", "pd"]\n"plant.m3" = {low = 4.0, high = 6.0}', "r.toml")  # fmt: skip
    draws = load_sweep_spec(r).runs()
    assert len(draws) == 20
    assert all(4.0 <= d.values["plant.m3"] < 6.0 for d in draws)
    assert {d.values["law"] for d in draws} == {"energy", "pd"}
    assert [d.run_id for d in load_sweep_spec(r).runs()] == [d.run_id for d in draws]  # the seed fixes the draws


def test_values_go_where_their_axis_names(tmp_path: Path) -> None:
    p = write_spec(tmp_path, EMULATOR + "\nfast_emulator = true",
                   'law = ["pd"]\n"faults.latency_s" = [0.03]\n"faults.jitter_dist" = ["gauss"]\n'
                   'wind = [[1.0, 0.0, 1.0, 0.0]]\nseed = [7]\n"gains.pd.k_p" = [[1.0, 2.0, 3.0, 4.0]]\n'
                   '"emulator.plant.tau_s" = [0.08]')  # fmt: skip
    spec = load_sweep_spec(p)
    rc = materialise(spec, spec.runs()[0].values)
    assert rc.law == "pd" and rc.scenario["mission"]["law"] == "pd"
    assert rc.scenario["gains"]["pd"]["k_p"] == [1.0, 2.0, 3.0, 4.0]
    assert rc.emulator is not None
    f = rc.emulator["faults"]
    assert f["latency_down_s"] == f["latency_up_s"] == 0.03 and f["jitter_dist"] == "gauss" and f["seed"] == 7
    assert rc.emulator["plant"] == {"wind_force_n": [1.0, 0.0, 1.0, 0.0], "tau_s": 0.08}
    assert rc.emulator["fidelity"]["land_detector"] == "contact"
    # The written files read back to the same documents (the run's subprocess reads them).
    assert tomllib.loads(rc.scenario_toml()) == rc.scenario
    assert tomllib.loads(rc.emulator_toml() or "") == rc.emulator


def test_the_3d_plant_takes_wind_and_seed_in_its_own_plant_table(tmp_path: Path) -> None:
    spec = load_sweep_spec(CONFIGS / "sweep_example.toml")
    assert spec.target == "emulator-3d" and len(spec.runs()) == 8
    rc = materialise(spec, {"wind": [0.0, 2.0, 0.0], "seed": 4, "plant.m3": 0.6})
    assert rc.scenario["plant"]["wind_enu_m_s"] == [0.0, 2.0, 0.0]
    assert rc.scenario["plant"]["seed"] == 4 and rc.scenario["plant"]["m3"] == 0.6
    assert rc.scenario["params"]["m3"] == read_toml(CONFIGS / "px4_payload.toml")["params"]["m3"]  # the model kept
    assert rc.emulator is not None and rc.emulator["plant"]["kind"] == "3d"


@pytest.mark.parametrize("name", ["px4_payload.toml", "paper_group1.toml", "emulator_3d.toml", "emulator.toml"])
def test_dump_toml_round_trips_the_shipped_configs(name: str) -> None:
    doc = read_toml(CONFIGS / name)
    assert tomllib.loads(dump_toml(doc)) == doc


@pytest.mark.parametrize(
    ("sweep", "axes", "needle"),
    [
        ('base = "paper_group1.toml"\ntarget = "emulater"', "", "sweep.target: must be one of"),
        ('base = "nope.toml"\ntarget = "offline"', "", "sweep.base: no such config file"),
        (OFFLINE, '"params.m3" = [5.0, -1.0]', "axes.params.m3[1]: value -1: params.m3: must be positive"),
        (OFFLINE, '"faults.loss" = [0.1]', "axes.faults.loss: link faults are the emulator's"),
        (EMULATOR, '"faults.los" = [0.1]', "did you mean faults.loss?"),
        (OFFLINE, '"parms.m3" = [5.0]', "unknown axis"),
        (OFFLINE, '"plant.m3" = {low = 1.0, high = 2.0}', 'needs mode = "random"'),
        (OFFLINE + '\nmode = "list"', 'law = ["pd"]\n"plant.m3" = [4.0, 5.0]', "must be of one length"),
        (OFFLINE + "\nrepets = 2", "", "sweep.repets: unknown key (did you mean repeats?)"),
        (OFFLINE, 'law = ["mpc"]', "axes.law[0]: value mpc"),
        (OFFLINE, "law = []", "axes.law: must give at least one value"),
        ('base = "px4_payload.toml"\ntarget = "emulator"', "", "use target = 'emulator-3d'"),
    ],
)
def test_bad_sweep_file_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], sweep: str,
                                           axes: str, needle: str) -> None:  # fmt: skip
    from mavlift.cli import main

    p = write_spec(tmp_path, sweep, axes)
    capsys.readouterr()
    code = main(["sweep", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert needle in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()  # nothing written for a bad file


def test_bad_flags_are_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mavlift.cli import main

    p = write_spec(tmp_path, OFFLINE, 'law = ["pd"]')
    for argv, needle in (
        (["--workers", "0"], "--workers must be between 1 and 256"),
        (["--timeout", "-3"], "--timeout must be a positive number"),
        (["--cluster", "localhost"], "--cluster must be a scheduler address"),
        (["--resume"], "--resume goes on with a sweep folder"),
        (["--resume", "--out", str(tmp_path / "none")], "holds no sweep"),
    ):
        capsys.readouterr()
        code = main(["sweep", str(p), *argv])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, (argv, err)
    with pytest.raises(ConfigError, match="not valid TOML"):
        bad = tmp_path / "bad.toml"
        bad.write_text("[sweep\n")
        load_sweep_spec(bad)


def test_store_rows_are_whole_and_resume_sees_only_done_runs(tmp_path: Path) -> None:
    path = tmp_path / "sweep.sqlite"
    with ResultStore(path, ["ax_law"], sweep="t") as store:
        store.write(RunRow("a", {"law": "pd"}, "done", exit_status="COMPLETE", success=True,
                           metrics={"final_error_m": 0.02, "peak_swing_deg": 3.0}), {"ax_law": "pd"})  # fmt: skip
        store.write(RunRow("b", {"law": "energy"}, "failed", reason="timeout"), {"ax_law": "energy"})
        assert store.finished_ids() == {"a"}
        store.write(RunRow("b", {"law": "energy"}, "done", exit_status="SWING_LIMIT", attempts=2),
                    {"ax_law": "energy"})  # fmt: skip
        assert store.finished_ids() == {"a", "b"} and store.count() == 2
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    rows = {r[0]: r[1:] for r in db.execute("SELECT run_id, ax_law, exit_status, final_error_m, attempts FROM runs")}
    assert rows == {"a": ("pd", "COMPLETE", 0.02, 1), "b": ("energy", "SWING_LIMIT", None, 2)}
    assert json.loads(db.execute("SELECT values_json FROM runs WHERE run_id = 'a'").fetchone()[0]) == {"law": "pd"}


def test_plot_of_a_sweep_folder_draws_each_axis_and_lists_the_worst_runs_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    from mavlift.cli import main

    with ResultStore(tmp_path / "sweep.sqlite", ["ax_law"]) as store:
        store.set_meta("spec", {"axes": ["law"]})
        for k, (law, ok, sw) in enumerate((("pd", True, 3.0), ("energy", True, 9.0), ("energy", False, 1.0))):
            m = {"peak_swing_deg": sw, "rms_swing_deg": sw / 3, "final_error_m": 0.01}
            row = RunRow(f"r{k}", {"law": law}, "done", exit_status="COMPLETE" if ok else "SWING_LIMIT", success=ok,
                         metrics=m, run_dir=f"runs/r{k}")  # fmt: skip
            store.write(row, {"ax_law": law})
        store.write(RunRow("r3", {"law": "pd"}, "failed", reason="timeout"), {"ax_law": "pd"})
    assert main(["plot", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.split()
    assert str(tmp_path / "sweep_law.png") in printed and (tmp_path / "sweep_law.png").stat().st_size > 10_000
    worst = (tmp_path / "worst_runs.txt").read_text().splitlines()[1:]
    # failed first, then the unsuccessful, then by peak swing, largest first
    assert [line.split()[0] for line in worst] == ["r3", "r2", "r1", "r0"]
    assert "runs/r2" in worst[1] and "timeout" in worst[0]
