"""The ``coolingtower`` command line, called in-process and as the installed console script."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import surrogates
from agents.controllers import make_controller
from coolingtower.cli import build_parser, main
from coolingtower_env.data.format import load_dataset
from helpers import run_recorded


def test_simulate_writes_a_dataset_with_metadata(tmp_path, capsys):
    out = tmp_path / "rich.parquet"
    assert main(["simulate", "--schedule", "rich", "--days", "0.5", "--seed", "3", "--out", str(out)]) == 0
    frame = load_dataset(out)
    assert len(frame) == 720
    assert frame.attrs["metadata"]["schedule"] == "rich" and frame.attrs["metadata"]["seed"] == 3
    assert "wrote 720 minutes" in capsys.readouterr().out


def test_simulate_csv_equals_parquet(tmp_path):
    for suffix in ("parquet", "csv"):
        assert main(["simulate", "--days", "0.25", "--out", str(tmp_path / f"d.{suffix}")]) == 0
    parquet, csv = load_dataset(tmp_path / "d.parquet"), load_dataset(tmp_path / "d.csv")
    pd.testing.assert_frame_equal(parquet, csv)


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--days", "-1", "--out", "x.parquet"], "days"),
    (["simulate", "--days", "1", "--out", "x.txt"], "suffix"),
    (["simulate", "--days", "1", "--noise-std-k", "-0.1", "--out", "x.parquet"], "noise_std_k"),
    (["evaluate", "--days", "1", "--preset", "nope"], "nope"),
])
def test_bad_arguments_exit_2_with_a_message(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_unknown_baseline_is_refused():
    with pytest.raises(SystemExit, match="unknown"):
        main(["evaluate", "--baseline", "thermostat,bogus", "--days", "1"])


def test_evaluate_prints_the_kpi_table_and_saves_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["evaluate", "--baseline", "thermostat", "--start", "2017-03-06", "--days", "1",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| fan_energy_mwh" in printed and "thermostat" in printed and "constant-mid" in printed
    assert {"kpis.csv", "kpis.md", "thermostat.png", "constant-mid.png", "basin_temp_comparison.png"} <= {
        path.name for path in out.iterdir()}
    # it names every file it wrote, and only those
    listed = [line.strip() for line in printed.splitlines() if line.startswith(f"  {out}")]
    assert sorted(listed) == sorted(str(path) for path in out.iterdir())


def test_evaluate_with_constant_price(tmp_path, capsys):
    assert main(["evaluate", "--baseline", "constant-max", "--days", "1", "--price", "100",
                 "--reward", "fan_energy"]) == 0
    assert "reward fan_energy" in capsys.readouterr().out


def test_console_script_is_installed():
    script = Path(sys.executable).with_name("coolingtower")  # installed next to the interpreter
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, check=False)
    assert result.returncode == 0 and "simulate" in result.stdout and "evaluate" in result.stdout


ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "stable_baselines3", "sb3_contrib", "scipy", "pandas", "matplotlib", "numba", "pvlib")
"""Modules that building the parser must not import (each handler imports what it runs)."""


def _imported_after(code: str) -> dict[str, bool]:
    """Which of :data:`HEAVY` and the project's packages a fresh interpreter has imported after ``code``."""
    watched = (*HEAVY, "coolingtower_env", "surrogates", "agents")
    probe = f"import json, sys\n{code}\nprint(json.dumps({{name: name in sys.modules for name in {watched!r}}}))"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(result.stdout)


def test_building_the_parser_imports_nothing_heavy():
    imported = _imported_after("from coolingtower.cli import build_parser\nbuild_parser()")
    assert not [name for name in HEAVY if imported[name]]
    assert imported["agents"] and imported["surrogates"]  # the probe sees the packages it builds from
    # each package's commands build on their own, importing no package above theirs
    env_only = _imported_after("import argparse\nfrom coolingtower_env.cli import COMMANDS\n"
                               "sub = argparse.ArgumentParser().add_subparsers()\n"
                               "for add in COMMANDS.values(): add(sub)")
    assert env_only["coolingtower_env"] and not env_only["surrogates"] and not env_only["agents"]
    surrogates_only = _imported_after("import argparse\nfrom surrogates.cli import COMMANDS\n"
                                      "sub = argparse.ArgumentParser().add_subparsers()\n"
                                      "for add in COMMANDS.values(): add(sub)")
    assert surrogates_only["surrogates"] and not surrogates_only["agents"]


def test_python_m_coolingtower_lists_the_commands_in_their_order():
    from coolingtower.cli import COMMAND_ORDER

    result = subprocess.run([sys.executable, "-m", "coolingtower", "--help"], capture_output=True, text=True,
                            check=False, cwd=ROOT)
    assert result.returncode == 0
    assert "{" + ",".join(COMMAND_ORDER) + "}" in result.stdout
    assert COMMAND_ORDER[:3] == ("simulate", "evaluate", "train-agent") and COMMAND_ORDER[-1] == "study"


def test_each_package_owns_its_commands_and_the_parser_assembles_them(monkeypatch):
    import agents.cli
    import coolingtower.cli
    import coolingtower_env.cli
    import surrogates.cli

    assert set(coolingtower_env.cli.COMMANDS) == {"simulate", "import-log", "synthetic-plant"}
    assert set(surrogates.cli.COMMANDS) == {"train-surrogate", "predict", "calibrate", "study"}
    assert set(agents.cli.COMMANDS) == {"evaluate", "train-agent", "evaluate-surrogate", "closed-loop", "benchmark",
                                        "tune", "export-policy", "advise"}
    assert list(coolingtower.cli.package_commands()) != list(coolingtower.cli.COMMAND_ORDER)  # the order is its own
    monkeypatch.setitem(agents.cli.COMMANDS, "simulate", agents.cli.add_tune_command)
    with pytest.raises(ValueError, match="'simulate' is added by both coolingtower_env.cli and agents.cli"):
        coolingtower.cli.build_parser()
    monkeypatch.undo()
    monkeypatch.setattr(coolingtower.cli, "COMMAND_ORDER", coolingtower.cli.COMMAND_ORDER[:-1])
    with pytest.raises(ValueError, match="COMMAND_ORDER .* must name each package subcommand"):
        coolingtower.cli.build_parser()


def test_the_model_registry_is_the_model_classes_and_the_cli_choices():
    from surrogates.checkpoint import CHECKPOINT_CLASSES
    from surrogates.cli import INPUT_SETS
    from surrogates.features import INPUT_SETS as FEATURE_SETS
    from surrogates.models import MODEL_CLASSES
    from surrogates.registry import LEARNED_KINDS, MODEL_KINDS, model_kind

    train = build_parser().parse_args(["train-surrogate", "--simulate", "--out", "x"])
    assert train.model == "phylstm_wf"
    assert tuple(MODEL_CLASSES) == LEARNED_KINDS and list(CHECKPOINT_CLASSES) == [m.kind for m in MODEL_KINDS.values()]
    for name, kind in MODEL_KINDS.items():
        assert kind.model_class().__name__ == kind.kind and model_kind(kind.kind) is kind is model_kind(name)
        assert kind.learned == (kind.kind in MODEL_CLASSES)
    with pytest.raises(ValueError, match="model must be one of"):
        model_kind("PhyLstm_wf")
    assert INPUT_SETS == tuple(FEATURE_SETS)


def test_train_surrogate_predict_and_evaluate_surrogate(tmp_path, capsys):
    out = tmp_path / "wf"
    assert main(["train-surrogate", "--model", "phylstm_wf", "--simulate", "--months", "0.05", "--validate-days", "0.5",
                 "--adam-iterations", "5", "--lbfgs-evaluations", "3", "--no-progress", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "trained PhyLSTM_WF on 2,160 minutes" in printed and "rich schedule" in printed and "paper schedule" in printed
    assert {"model.safetensors", "loss.csv", "summary.json", "validation_rich.csv", "validation_paper.csv"} <= {
        path.name for path in out.iterdir()}
    losses = pd.read_csv(out / "loss.csv")
    assert list(losses["phase"].unique()) == ["adam", "lbfgs"] and len(losses) >= 8

    assert main(["predict", "--model", str(out / "model.safetensors"), "--start", "2017-03-01", "--days", "0.25",
                 "--out", str(tmp_path / "pred")]) == 0
    assert "PhyLSTM_WF free run" in capsys.readouterr().out
    prediction = pd.read_csv(tmp_path / "pred" / "prediction.csv")
    assert len(prediction) == 360 and prediction["abs_error_k"].notna().all()
    assert (tmp_path / "pred" / "prediction.png").read_bytes()[:4] == b"\x89PNG"

    assert main(["evaluate-surrogate", "--model", str(out / "model.safetensors"), "--days", "2017-03-01",
                 "--length-days", "0.25", "--sequences", "random,thermostat", "--out", str(tmp_path / "cmp")]) == 0
    assert "| random |" in capsys.readouterr().out
    metrics = pd.read_csv(tmp_path / "cmp" / "metrics.csv").set_index("sequence")
    assert metrics.index.tolist() == ["random", "thermostat"]
    assert (tmp_path / "cmp" / "overlay_random.png").is_file()
    # the thermostat row, recomputed: the thermostat on the truth, its actions replayed on the surrogate
    truth = gym.make("CoolingTower-v0")
    truth_log, actions = run_recorded(truth, make_controller("thermostat", truth), start="2017-03-01", days=0.25)
    surrogate = gym.make("CoolingTowerSurrogate-v0", model_path=out / "model.safetensors")
    surrogate.reset(options={"start": "2017-03-01"})
    predicted = [surrogate.step(action.astype(np.float32))[4]["basin_temp_c"] for action in actions]
    error = np.abs(truth_log.column("basin_temp_c") - np.array(predicted))
    assert error.mean() > 0.0  # 5 Adam iterations do not make a perfect model
    assert metrics.loc["thermostat", "mae_basin_temp_k_run"] == pytest.approx(error.mean(), rel=1e-9)
    assert metrics.loc["thermostat", "mae_basin_temp_k_1h"] == pytest.approx(error[:4].mean(), rel=1e-9)


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory):
    """A day of paper-schedule data written by ``coolingtower simulate`` (seed 5: not train-surrogate's default)."""
    path = tmp_path_factory.mktemp("data") / "paper_seed5.parquet"
    assert main(["simulate", "--schedule", "paper", "--days", "1", "--seed", "5", "--out", str(path)]) == 0
    return path


@pytest.mark.parametrize("model, kind", [("nn", "NN"), ("lstm", "LSTM"), ("phynn", "PhyNN"),
                                         ("phylstm_wof", "PhyLSTM_WOF"), ("greybox", "GreyBox")])
def test_train_surrogate_from_a_data_file_for_every_other_model(dataset_file, tmp_path, capsys, model, kind):
    """``train-surrogate --data FILE --model KIND``: trains that kind on the file's first rows and
    validates on the file's own continuation (its rows after training) and on the other schedule."""
    out = tmp_path / model
    assert main(["train-surrogate", "--model", model, "--data", str(dataset_file), "--months", "0.025",
                 "--validate-days", "0.25", "--adam-iterations", "3", "--lbfgs-evaluations", "2",
                 "--batch-windows", "16", "--lbfgs-windows", "16", "--no-progress", "--out", str(out)]) == 0
    assert f"trained {kind} on 1,080 minutes" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"] == kind
    assert (summary["data"]["seed"], summary["data"]["schedule"], summary["data"]["train_minutes"]) == (5, "paper", 1080)
    assert set(summary["validation"]) == {"paper", "rich"}
    validation = pd.read_csv(out / "validation_paper.csv")
    frame = load_dataset(dataset_file)
    np.testing.assert_allclose(validation["basin_temp_truth_c"], frame["basin_temp_c"].to_numpy()[1080:1440],
                               rtol=1e-12)
    assert type(surrogates.load(out / "model.safetensors", kind=kind)).__name__ == kind
    if kind == "GreyBox":
        assert not (out / "loss.csv").exists()
    else:
        losses = pd.read_csv(out / "loss.csv")
        assert (losses["phase"] == "adam").sum() == 3 and "lbfgs" in set(losses["phase"])


def test_train_surrogate_refuses_bad_input(tmp_path, capsys):
    assert main(["train-surrogate", "--simulate", "--months", "-1", "--out", str(tmp_path / "x")]) == 2
    assert "months" in capsys.readouterr().err


def test_evaluate_on_the_surrogate_writes_kpis_per_day(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["evaluate", "--env", "surrogate", "--baseline", "thermostat", "--start", "2017-10-11", "--days", "2",
                 "--out", str(out)]) == 0
    assert "on the surrogate env" in capsys.readouterr().out
    per_day = pd.read_csv(out / "kpis_per_day.csv")
    assert per_day["day"].tolist() == ["2017-10-11", "2017-10-12"] * 2
    assert (per_day["steps"] == 96).all()
    totals = pd.read_csv(out / "kpis.csv").set_index("controller")
    by_controller = per_day.groupby("controller")["cost_eur"].sum()
    assert by_controller["thermostat"] == pytest.approx(totals.loc["thermostat", "cost_eur"])
    assert main(["evaluate", "--env", "nope", "--days", "1"]) == 2


def test_evaluate_refuses_agents_of_different_env_versions():
    from types import SimpleNamespace

    from agents.cli import _agents_env_version

    v0, v1 = SimpleNamespace(env_id="CoolingTower-v0"), SimpleNamespace(env_id="CoolingTowerSurrogate-v1")
    assert _agents_env_version([]) == "v0" and _agents_env_version([v1, v1]) == "v1"
    with pytest.raises(SystemExit, match=r"different env versions \['v0', 'v1'\]"):
        _agents_env_version([v0, v1])
